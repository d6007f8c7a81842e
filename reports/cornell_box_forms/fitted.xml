<?xml version="1.0" encoding="utf-8"?>
<!-- scene.xml with fitted materials replaced by phongval_phong (classic): green, largebox, red_diffuse, smallbox, white -->
<scene version="3.0.0">
    <path value="../../reference_scenes/public/cornell_box_forms/assets" />
    <path value="../../reference_scenes/public/cornell_box_forms" />
    <default name="spp" value="64" />
    <default name="res" value="256" />
    <default name="geometry" value="geometry" />
    <integrator type="path" />
    <sensor type="perspective">
        <string name="fov_axis" value="smaller" />
        <float name="near_clip" value="0.001" />
        <float name="far_clip" value="100.0" />
        <float name="fov" value="39.3077" />
        <transform name="to_world">
            <lookat origin="0, 0, 3.90" target="0, 0, 0" up="0, 1, 0" />
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp" />
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res" />
            <integer name="height" value="$res" />
            <rfilter type="tent" />
        </film>
    </sensor>
    <bsdf type="twosided" id="white">
        <bsdf type="phongval_phong">
            <rgb name="k_d" value="0.2819617633414723, 0.22245372122498852, 0.21212871398415717" />
            <rgb name="k_s" value="0.0, 0.0, 0.0" />
            <float name="n" value="1.0" />
            <string name="variant" value="classic" />
        </bsdf>
    </bsdf>
    <bsdf type="phongval_phong" id="green">
        <rgb name="k_d" value="0.033556546265949935, 0.12031476881265472, 0.024326833377927463" />
        <rgb name="k_s" value="0.0, 0.0, 0.0" />
        <float name="n" value="1.0" />
        <string name="variant" value="classic" />
    </bsdf>
    <bsdf type="phongval_phong" id="red_diffuse">
        <rgb name="k_d" value="0.18145828075315037, 0.013691621712291387, 0.01412360034657969" />
        <rgb name="k_s" value="0.0, 0.0, 0.0" />
        <float name="n" value="1.0" />
        <string name="variant" value="classic" />
    </bsdf>
    <alias id="red_diffuse" as="red" />
    <shape type="rectangle" id="light">
        <transform name="to_world">
            <scale value="0.23, 0.19, 0.19" />
            <rotate x="1" angle="90" />
            <translate value="0.0, 0.99, 0.01" />
        </transform>
        <ref id="white" />
        <emitter type="area">
            <rgb name="radiance" value="18.387, 13.9873, 6.75357" />
        </emitter>
    </shape>
    <shape type="serialized" id="floor">
        <string name="filename" value="../../reference_scenes/public/cornell_box_forms/assets/meshes/floor.serialized" />
        <ref id="white" />
    </shape>
    <shape type="rectangle" id="ceiling">
        <transform name="to_world">
            <rotate x="1" angle="90" />
            <translate value="0.0, 1.0, 0.0" />
        </transform>
        <ref id="white" />
    </shape>
    <shape type="obj" id="back">
        <string name="filename" value="../../reference_scenes/public/cornell_box_forms/assets/meshes/back.obj" />
        <ref id="white" />
    </shape>
    <shape type="rectangle" id="green-wall">
        <transform name="to_world">
            <rotate y="1" angle="-90" />
            <translate value="1.0, 0.0, 0.0" />
        </transform>
        <ref id="green" />
    </shape>
    <shape type="rectangle" id="red-wall">
        <transform name="to_world">
            <rotate y="1" angle="90" />
            <translate value="-1.0, 0.0, 0.0" />
        </transform>
        <ref id="red" />
    </shape>
    <shape type="ply">
        <string name="filename" value="../../reference_scenes/public/cornell_box_forms/assets/meshes/smallbox.ply" />
        <bsdf type="phongval_phong">
            <rgb name="k_d" value="0.2819617633414723, 0.22245372122498852, 0.21212871398415717" />
            <rgb name="k_s" value="0.0, 0.0, 0.0" />
            <float name="n" value="1.0" />
            <string name="variant" value="classic" />
        </bsdf>
    </shape>
    <shape type="obj">
        <string name="filename" value="../../reference_scenes/public/cornell_box_forms/assets/meshes/largebox.obj" />
        <bsdf type="twosided">
            <bsdf type="phongval_phong">
                <rgb name="k_d" value="0.2819617633414723, 0.22245372122498852, 0.21212871398415717" />
                <rgb name="k_s" value="0.0, 0.0, 0.0" />
                <float name="n" value="1.0" />
                <string name="variant" value="classic" />
            </bsdf>
        </bsdf>
    </shape>
</scene>
