<?xml version="1.0" encoding="utf-8"?>
<!-- plastic_and_clay_room.xml with fitted materials replaced by phongval_phong (classic): blue_plastic, clay, walls -->
<scene version="3.0.0">
    <integrator type="path">
        <integer name="max_depth" value="6" />
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="65" />
        <transform name="to_world">
            <lookat origin="0, 2, 2.9" target="0, 0.9, 0" up="0, 1, 0" />
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="2048" />
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="320" />
            <integer name="height" value="240" />
            <rfilter type="box" />
        </film>
    </sensor>
    <bsdf type="twosided" id="walls">
        <bsdf type="phongval_phong">
            <rgb name="k_d" value="0.3590078623799141, 0.3572076462121678, 0.36052769170942195" />
            <rgb name="k_s" value="0.011562579130804473, 0.01110607390422857, 0.010097577999796084" />
            <float name="n" value="0.26724233709102413" />
            <string name="variant" value="classic" />
        </bsdf>
    </bsdf>
    <shape type="cube" id="room">
        <transform name="to_world">
            <scale x="3" y="2" z="3" />
            <translate y="2" />
        </transform>
        <ref id="walls" />
    </shape>
    <bsdf type="phongval_phong" id="clay">
        <rgb name="k_d" value="0.3119648462499068, 0.22392113193507626, 0.13626980513957315" />
        <rgb name="k_s" value="0.03491174630584776, 0.024462969240001978, 0.013687007618241563" />
        <float name="n" value="0.2897968368260921" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="clay_ball">
        <point name="center" value="-0.95, 0.7, 0" />
        <float name="radius" value="0.7" />
        <ref id="clay" />
    </shape>
    <bsdf type="phongval_phong" id="blue_plastic">
        <rgb name="k_d" value="0.11662899006826792, 0.157682843769454, 0.2799191953233981" />
        <rgb name="k_s" value="0.13830218081389647, 0.1433319612346531, 0.15815265908691886" />
        <float name="n" value="13.315091093526187" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="plastic_ball">
        <point name="center" value="0.95, 0.7, 0" />
        <float name="radius" value="0.7" />
        <ref id="blue_plastic" />
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="0.5, 3.5, 1.5" />
        <rgb name="intensity" value="20, 20, 20" />
    </emitter>
</scene>
